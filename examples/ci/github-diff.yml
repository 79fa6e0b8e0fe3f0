# What a pull request changed in each motion file, posted as a pull-request comment.
# Copy to .github/workflows/motion-diff.yml.
#
# `kaihara-kf diff --base <base commit>` compares every changed clip with its version at the
# pull request's base (git cat-file, no network), writes one Markdown summary (a verdict line
# per changed clip, the table of changed frame ranges, body parts and joints, the picture;
# unchanged clips counted) and a picture per changed clip: NEW drawn over OLD's ghost at the
# frames of largest change, with the deviation over time below.
#
# The pictures are pushed to the branch named in IMAGES_BRANCH (created on first use) so the
# comment can show them; set IMAGES_BRANCH to "" to skip that (the comment then has no
# pictures and the images are in the workflow artifact). The comment is updated in place on
# every push to the pull request (found by its first line, a hidden marker).
name: motion diff

on:
  pull_request:
    paths:
      - "**/*.amc"
      - "**/*.bvh"
      - "**/*.asf"

permissions:
  contents: write        # push the pictures to IMAGES_BRANCH (read is enough without it)
  pull-requests: write   # the comment

env:
  IMAGES_BRANCH: motion-diff-images
  MARKER: "<!-- kaihara-kf motion diff -->"

jobs:
  diff:
    runs-on: ubuntu-24.04
    steps:
      - uses: actions/checkout@v4
        with:
          fetch-depth: 0   # the base commit must be in the clone

      - uses: actions/setup-python@v5
        with:
          python-version: "3.12"

      - name: Install kaihara-kf and headless OpenGL
        run: |
          sudo apt-get update
          sudo apt-get install -y --no-install-recommends libosmesa6 fonts-dejavu-core
          pip install '.[render]'   # this repository; elsewhere: the published package with the render extra

      - name: Compare the changed clips with the base
        id: diff
        env:
          BASE: ${{ github.event.pull_request.base.sha }}
          PR: ${{ github.event.pull_request.number }}
          HEAD_SHA: ${{ github.event.pull_request.head.sha }}
          REPO: ${{ github.repository }}
        run: |
          set +e
          image_url=""
          if [ -n "$IMAGES_BRANCH" ]; then
            image_url="https://github.com/$REPO/raw/$IMAGES_BRANCH/pr-$PR/$HEAD_SHA"
          fi
          { echo "$MARKER"; } > comment.md
          kaihara-kf diff --base "$BASE" -o motion-diff --markdown motion-diff/summary.md \
            ${image_url:+--image-url "$image_url"}
          status=$?
          echo "status=$status" >> "$GITHUB_OUTPUT"
          cat motion-diff/summary.md >> comment.md 2>/dev/null
          # 0: nothing changed, 1: clips changed (the normal case for such a pull request),
          # 3: some clips could not be read (listed in the summary); anything else is a broken run.
          if [ "$status" -gt 1 ] && [ "$status" -ne 3 ]; then exit "$status"; fi
          exit 0

      - name: Upload the pictures
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: motion-diff
          path: motion-diff/
          if-no-files-found: ignore

      - name: Publish the pictures for the comment
        if: env.IMAGES_BRANCH != '' && hashFiles('motion-diff/**/*.png') != ''
        env:
          PR: ${{ github.event.pull_request.number }}
          HEAD_SHA: ${{ github.event.pull_request.head.sha }}
        run: |
          dest="$RUNNER_TEMP/images"
          git config --global user.name "motion-diff bot"
          git config --global user.email "motion-diff@users.noreply.github.com"
          if git fetch --depth 1 origin "$IMAGES_BRANCH"; then
            git worktree add "$dest" FETCH_HEAD
            git -C "$dest" checkout -B "$IMAGES_BRANCH"
          else
            git worktree add --detach "$dest"
            git -C "$dest" checkout --orphan "$IMAGES_BRANCH"
            git -C "$dest" rm -rfq .
          fi
          mkdir -p "$dest/pr-$PR/$HEAD_SHA"
          (cd motion-diff && find . -name '*.png' -exec cp --parents {} "$dest/pr-$PR/$HEAD_SHA/" \;)
          git -C "$dest" add "pr-$PR/$HEAD_SHA"
          git -C "$dest" commit -qm "motion diff pictures for #$PR at $HEAD_SHA"
          git -C "$dest" push origin "HEAD:$IMAGES_BRANCH"

      - name: Job summary
        if: always()
        run: if [ -f motion-diff/summary.md ]; then cat motion-diff/summary.md >> "$GITHUB_STEP_SUMMARY"; fi

      - name: Post or update the pull-request comment
        if: hashFiles('motion-diff/summary.md') != ''
        env:
          GH_TOKEN: ${{ github.token }}
          PR: ${{ github.event.pull_request.number }}
          REPO: ${{ github.repository }}
        run: |
          id=$(gh api "repos/$REPO/issues/$PR/comments" --paginate \
                 --jq ".[] | select(.body | startswith(\"$MARKER\")) | .id" | tail -n 1)
          if [ -n "$id" ]; then
            gh api --method PATCH "repos/$REPO/issues/comments/$id" -F body=@comment.md > /dev/null
          else
            gh pr comment "$PR" --body-file comment.md
          fi

      - name: Fail when some clips could not be read
        if: steps.diff.outputs.status == '3'
        run: |
          echo "::error::some motion files could not be read; see the job summary"
          exit 1
