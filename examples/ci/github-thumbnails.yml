# Keyframe thumbnails for the motion files a pull request changes.
# Copy to .github/workflows/thumbnails.yml. The job summary shows the table
# (clip, frames, duration, keyframes, warnings, failures); the images are in the
# "keyframe-thumbnails" artifact linked from the summary. To also post the table as
# a pull-request comment, set the repository variable THUMBNAILS_COMMENT to "true"
# (pull requests from forks get a read-only token: there the comment job fails).
#
# The actions are pinned to full commit SHAs (a tag can be moved; a commit cannot),
# the release each one is in the comment beside it; update SHA and comment together.
name: keyframe thumbnails

on:
  pull_request:
    paths:
      - "**/*.amc"
      - "**/*.bvh"
      - "**/*.asf"

permissions: {}   # none by default; each job asks for what it needs

jobs:
  thumbnails:
    runs-on: ubuntu-24.04
    permissions:
      contents: read   # check out the code
    outputs:
      status: ${{ steps.thumbs.outputs.status }}
    steps:
      - uses: actions/checkout@3d3c42e5aac5ba805825da76410c181273ba90b1 # v7.0.1
        with:
          fetch-depth: 0   # the history back to the merge base, for git diff
          persist-credentials: false

      - uses: actions/setup-python@5fda3b95a4ea91299a34e894583c3862153e4b97 # v7.0.0
        with:
          python-version: "3.12"

      - name: Install kaihara-kf and headless OpenGL
        run: |
          sudo apt-get update
          sudo apt-get install -y --no-install-recommends libosmesa6 fonts-dejavu-core
          pip install '.[render]'   # this repository; elsewhere: the published package with the render extra

      - name: Render thumbnails of the changed clips
        id: thumbs
        env:
          BASE: ${{ github.event.pull_request.base.sha }}
          HEAD: ${{ github.event.pull_request.head.sha }}
        run: |
          set +e
          # Three dots: what the pull request changed since it left the base branch (from the
          # merge base), not what changed on the base branch since. Added, copied, modified and
          # renamed files only; deleted ones would be noted and skipped anyway.
          git diff --name-only --diff-filter=ACMR "$BASE...$HEAD" \
            | kaihara-kf thumbnail - -o thumbs --markdown thumbs/summary.md
          status=$?
          echo "status=$status" >> "$GITHUB_OUTPUT"
          # 0: all rendered, 3: some clips failed (listed in the summary); anything else is a broken run.
          if [ "$status" -ne 0 ] && [ "$status" -ne 3 ]; then exit "$status"; fi
          exit 0

      - name: Upload the images
        id: upload
        if: always()
        uses: actions/upload-artifact@bbbca2ddaa5d8feaa63e36b76fdaad77386f024f # v7.0.0
        with:
          name: keyframe-thumbnails
          path: thumbs/
          if-no-files-found: ignore

      - name: Job summary
        if: always()
        env:
          ARTIFACT_URL: ${{ steps.upload.outputs.artifact-url }}
        run: |
          if [ -f thumbs/summary.md ]; then cat thumbs/summary.md >> "$GITHUB_STEP_SUMMARY"; fi
          if [ -n "$ARTIFACT_URL" ]; then
            echo "" >> "$GITHUB_STEP_SUMMARY"
            echo "Images: [keyframe-thumbnails artifact]($ARTIFACT_URL)" >> "$GITHUB_STEP_SUMMARY"
          fi

      - name: Fail when some clips failed
        if: steps.thumbs.outputs.status == '3'
        run: |
          echo "::error::some motion files could not be summarised; see the job summary"
          exit 1

  comment:
    # A job of its own, so that only this one holds a token that can write to the pull request.
    needs: thumbnails
    # always(): a run where some clips failed (status 3) fails the first job, and is worth a comment too.
    if: >-
      always() && vars.THUMBNAILS_COMMENT == 'true'
      && (needs.thumbnails.outputs.status == '0' || needs.thumbnails.outputs.status == '3')
    runs-on: ubuntu-24.04
    permissions:
      pull-requests: write   # post the comment
    steps:
      - uses: actions/download-artifact@3e5f45b2cfb9172054b4087a40e8e0b5a5461e7c # v8.0.1
        with:
          name: keyframe-thumbnails
          path: thumbs

      - name: Comment on the pull request
        if: hashFiles('thumbs/summary.md') != ''
        env:
          GH_TOKEN: ${{ github.token }}
          GH_REPO: ${{ github.repository }}
          PR: ${{ github.event.pull_request.number }}
        run: gh pr comment "$PR" --body-file thumbs/summary.md
